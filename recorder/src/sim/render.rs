//! Draws the robot over a scene's pre-rendered background and produces the
//! camera's `bgra8` image with exposure, colour temperature and sensor noise,
//! plus the visible pixel count of each robot part (the ground truth). A
//! scene's moving things ([`crate::sim::life`]) are drawn with the robot,
//! each frame as they are at its instant, hiding it where they are nearer.

use selfsense_body::camera::{CameraModel, Eye};
use selfsense_body::math::{Pose, Vec3};
use selfsense_body::probe::{Lighting, RobotShape, draw_robot, robot_shapes};
use selfsense_body::raster::{Intrinsics, Target};
use selfsense_body::rng::Rng;
use selfsense_body::robot::RobotModel;

use crate::error::Result;
use crate::sim::jpeg::JpegLoss;
use crate::sim::life::{Life, MOVER_ID, MoverLight};
use crate::sim::scene::Scene;
use crate::sim::shadow::{self, ShadowCaster};

/// Sides of the cylinders the primitives look draws the robot with.
pub const CYLINDER_SEGMENTS: usize = 20;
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
    /// Part id of every pixel (0 = the still scene, [`MOVER_ID`] = a moving
    /// thing of it), for tests and overlays.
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
    effects: Effects,
    /// The scene's moving things, when it has any.
    life: Option<Life>,
}

impl Renderer {
    /// Prepares a session: places the camera with the head at rest (Baxter's
    /// head stays still during capture, as in the paper), renders the
    /// scene's background for both eyes, and builds the robot's meshes (its
    /// primitives; [`Self::with_shapes`] takes any look's shapes).
    pub fn new(robot: &RobotModel, camera: &CameraModel, scene: &Scene, seed: u64) -> Result<Self> {
        let shapes = robot_shapes(robot, CYLINDER_SEGMENTS);
        Self::with_shapes(robot, camera, scene, shapes, seed)
    }

    /// As [`Self::new`], drawing the robot as `shapes` (from
    /// [`selfsense_body::meshes::look_shapes`]: the primitives or Baxter's
    /// meshes).
    pub fn with_shapes(
        robot: &RobotModel,
        camera: &CameraModel,
        scene: &Scene,
        shapes: Vec<RobotShape>,
        seed: u64,
    ) -> Result<Self> {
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
        let mut rng = Rng::new(seed, 0x401CE);
        let n = w * h * 4 + 8192;
        let noise = (0..n)
            .map(|_| (rng.normal() * NOISE_SIGMA).round().clamp(-127.0, 127.0) as i8)
            .collect();
        let warmth = scene.warmth as f32;
        let life = (!scene.life.is_empty()).then(|| {
            let light = MoverLight {
                ambient: scene.ambient,
                key_intensity: scene.key_intensity,
                key_light: scene.key_light,
            };
            Life::schedule(&scene.life, light, seed)
        });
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
            effects: Effects::default(),
            life,
        })
    }

    /// The scene's moving things as scheduled for this session (`None`
    /// when nothing in it moves).
    #[must_use]
    pub fn life(&self) -> Option<&Life> {
        self.life.as_ref()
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
    /// picks this frame's noise. The scene's moving things are drawn as at
    /// the session's start.
    pub fn render(
        &mut self,
        eye: Eye,
        link_poses: &[Pose],
        exposure: f32,
        noise_seed: u64,
    ) -> RenderedImage {
        let e = eye as usize;
        let _ = self.draw_shaded(e, link_poses, 0.0);
        self.compose(e, exposure, noise_seed)
    }

    /// Draws the scene's moving things as at `scene_secs` and the robot at
    /// `link_poses`, shaded, into the work target over eye `e`'s background
    /// depth; returns the lighting the robot was shaded with.
    fn draw_shaded(&mut self, e: usize, link_poses: &[Pose], scene_secs: f64) -> Lighting {
        let camera_from_base = self.camera_from_base[e];
        self.work
            .inv_depth
            .copy_from_slice(&self.backgrounds[e].inv_depth);
        self.work.ids.fill(0);
        if let Some(life) = &self.life {
            life.draw(
                &mut self.work,
                &self.intrinsics,
                &camera_from_base,
                scene_secs,
            );
        }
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
        lighting
    }

    fn compose(&self, eye: usize, exposure: f32, noise_seed: u64) -> RenderedImage {
        self.compose_with_gain(eye, self.channel_gain.map(|g| g * exposure), noise_seed)
    }

    /// The background exposed with each channel's `gain`, noise added, and
    /// the robot's pixels drawn over.
    fn compose_with_gain(&self, eye: usize, gain: [f32; 3], noise_seed: u64) -> RenderedImage {
        let n = self.work.width * self.work.height;
        let offset = (selfsense_body::splitmix64(noise_seed) % 8192) as usize;
        let noise = &self.noise[offset..offset + n * 4];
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
        // Ids 1..=4 are the parts; a surface of no part (the torso in the
        // mesh look, `UNCOUNTED_ID`) is drawn and counted as none.
        let mut counts = [0u32; 5];
        for (i, &id) in self.work.ids.iter().enumerate() {
            if id == 0 {
                continue;
            }
            if let Some(count) = counts.get_mut(usize::from(id)) {
                *count += 1;
            }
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

    /// Renders `eye` as [`Self::render`] does, with the rig's effects of
    /// `look`: white balance, shadows on the background, motion blur (the
    /// robot's pixels blended over the exposure's instants) and JPEG. The
    /// visible pixels and ids are those of the capture instant (`link_poses`).
    pub fn render_with(
        &mut self,
        eye: Eye,
        link_poses: &[Pose],
        look: &FrameLook<'_>,
        noise_seed: u64,
    ) -> RenderedImage {
        let e = eye as usize;
        let lighting = self.draw_shaded(e, link_poses, look.scene_secs);
        let gain: [f32; 3] =
            std::array::from_fn(|c| self.channel_gain[c] * look.exposure * look.white_balance[c]);
        let mut image = self.compose_with_gain(e, gain, noise_seed);
        if !look.shadowed.is_empty() || !look.blur_poses.is_empty() {
            self.apply_effects(e, look, gain, noise_seed, &lighting, &mut image.bgra);
        }
        if look.jpeg_quality > 0 {
            let (w, h) = (self.work.width, self.work.height);
            let jpeg = match &mut self.effects.jpeg {
                Some((quality, jpeg)) if *quality == look.jpeg_quality => jpeg,
                slot => {
                    &mut slot
                        .insert((look.jpeg_quality, JpegLoss::new(w, h, look.jpeg_quality)))
                        .1
                }
            };
            jpeg.apply(&mut image.bgra);
        }
        image
    }

    /// Shadows and motion blur over a composed image of the capture instant.
    fn apply_effects(
        &mut self,
        eye: usize,
        look: &FrameLook<'_>,
        gain: [f32; 3],
        noise_seed: u64,
        lighting: &Lighting,
        bgra: &mut [u8],
    ) {
        let (w, h) = (self.work.width, self.work.height);
        let n = w * h;
        let offset = (selfsense_body::splitmix64(noise_seed) % 8192) as usize;
        let noise = &self.noise[offset..offset + n * 4];
        let background = &self.backgrounds[eye].color;
        let effects = &mut self.effects;
        if effects.shade.len() != n {
            effects.shade = vec![1.0; n];
        }
        // Shadows: the background pixels the robot leaves uncovered (the
        // exposed value truncated, as the background's table has it).
        for &(pixel, factor) in look.shadowed {
            let i = pixel as usize;
            effects.shade[i] = factor;
            if self.work.ids[i] != 0 {
                continue;
            }
            let bg = background[i];
            for (k, c) in [2, 1, 0].into_iter().enumerate() {
                let lit = (f32::from(bg[c]) * gain[c] * factor).min(512.0) as i16;
                bgra[4 * i + k] = (lit + i16::from(noise[4 * i + k])).clamp(0, 255) as u8;
            }
        }
        if !look.blur_poses.is_empty() {
            // The further instants are drawn at half the resolution: they
            // are only ever averaged, and a quarter of the pixels costs a
            // quarter of the drawing.
            let (hw, hh) = (w.div_ceil(2), h.div_ceil(2));
            let half = effects.blur[eye].get_or_insert_with(|| {
                let depth = &self.backgrounds[eye].inv_depth;
                let mut target = Target::new(hw, hh);
                for (i, d) in target.inv_depth.iter_mut().enumerate() {
                    let (x, y) = (2 * (i % hw), 2 * (i / hw));
                    // The nearest surface of the four: nothing of the
                    // robot shows through a surface in front of it.
                    *d = [(x, y), (x + 1, y), (x, y + 1), (x + 1, y + 1)]
                        .iter()
                        .filter(|(x, y)| *x < w && *y < h)
                        .map(|(x, y)| depth[y * w + x])
                        .fold(0.0, f32::max);
                }
                HalfTarget {
                    background: target.inv_depth.clone(),
                    targets: Vec::new(),
                    template: target,
                    dirty: Vec::new(),
                }
            });
            let intrinsics = Intrinsics {
                fx: self.intrinsics.fx / 2.0,
                fy: self.intrinsics.fy / 2.0,
                cx: self.intrinsics.cx / 2.0,
                cy: self.intrinsics.cy / 2.0,
            };
            let camera_from_base = self.camera_from_base[eye];
            let mut union = Rect::of_robot(&self.work.ids, w);
            for (k, poses) in look.blur_poses.iter().enumerate() {
                if half.targets.len() <= k {
                    half.targets.push(half.template.clone());
                    half.dirty.push(None);
                }
                let target = &mut half.targets[k];
                // Only what this target drew last time needs the background back.
                if let Some(dirty) = half.dirty[k].take() {
                    for y in dirty.y0..dirty.y1 {
                        let row = y * hw + dirty.x0..y * hw + dirty.x1;
                        target.inv_depth[row.clone()]
                            .copy_from_slice(&half.background[row.clone()]);
                        target.ids[row].fill(0);
                    }
                }
                draw_robot(
                    target,
                    &intrinsics,
                    &self.shapes,
                    &camera_from_base,
                    poses,
                    Some(lighting),
                );
                if let Some(rect) = Rect::of_robot(&target.ids, hw) {
                    half.dirty[k] = Some(rect);
                    let full = Rect {
                        x0: 2 * rect.x0,
                        x1: (2 * rect.x1).min(w),
                        y0: 2 * rect.y0,
                        y1: (2 * rect.y1).min(h),
                    };
                    union = Some(union.map_or(full, |u| u.union(full)));
                }
            }
            // Each pixel the robot crossed: the mean of what the instants show.
            let instants = (1 + look.blur_poses.len()) as f32;
            let targets = &half.targets[..look.blur_poses.len()];
            if let Some(rect) = union {
                for y in rect.y0..rect.y1 {
                    for x in rect.x0..rect.x1 {
                        let i = y * w + x;
                        let j = (y / 2) * hw + x / 2;
                        let mut sum = [0.0f32; 3];
                        let mut hits = 0.0f32;
                        // A moving thing of the scene stands still during
                        // the exposure: the robot blurs over it only where
                        // it passes in front.
                        let mover = self.work.ids[i] == MOVER_ID;
                        if self.work.ids[i] != 0 && !mover {
                            sum = self.work.color[i];
                            hits = 1.0;
                        }
                        for target in targets {
                            if target.ids[j] != 0
                                && (!mover || target.inv_depth[j] > self.work.inv_depth[i])
                            {
                                let c = target.color[j];
                                sum = [sum[0] + c[0], sum[1] + c[1], sum[2] + c[2]];
                                hits += 1.0;
                            }
                        }
                        if hits == 0.0 {
                            continue;
                        }
                        let bg = background[i];
                        let rest = (instants - hits) * effects.shade[i];
                        for (k, c) in [2, 1, 0].into_iter().enumerate() {
                            let linear = if mover {
                                (sum[c] + (instants - hits) * self.work.color[i][c]) / instants
                            } else {
                                (sum[c] + rest * f32::from(bg[c])) / instants
                            };
                            bgra[4 * i + k] = (linear * gain[c] + f32::from(noise[4 * i + k]))
                                .clamp(0.0, 255.0)
                                as u8;
                        }
                    }
                }
            }
        }
        for &(pixel, _) in look.shadowed {
            effects.shade[pixel as usize] = 1.0;
        }
    }

    /// Draws the robot's ids and depth alone into `target` through
    /// `intrinsics` from `camera_from_base` (a shadow map's view).
    pub fn draw_ids(
        &self,
        target: &mut Target,
        intrinsics: &Intrinsics,
        camera_from_base: &Pose,
        link_poses: &[Pose],
    ) {
        draw_robot(
            target,
            intrinsics,
            &self.shapes,
            camera_from_base,
            link_poses,
            None,
        );
    }

    /// The key light's shadow caster for this session's scene as both eyes
    /// see it; `strength` is the share of the key light the arms block.
    #[must_use]
    pub fn shadow_caster(&self, strength: f64) -> ShadowCaster {
        let backgrounds: Vec<shadow::Background<'_>> = (0..2)
            .map(|e| shadow::Background {
                base_from_eye: self.camera_from_base[e].inverse(),
                intrinsics: self.intrinsics,
                width: self.work.width,
                inv_depth: &self.backgrounds[e].inv_depth,
            })
            .collect();
        ShadowCaster::new(
            &backgrounds,
            self.key_light_base,
            f64::from(self.ambient),
            f64::from(self.key_intensity),
            strength,
        )
    }
}

/// What rendering a frame takes beyond the robot's pose at its capture
/// instant: the exposure, and the rig's effects on the image.
#[derive(Debug, Clone, Copy)]
pub struct FrameLook<'a> {
    /// Brightness: the session's gain times the auto-exposure's drift.
    pub exposure: f32,
    /// Red, green and blue gains of the white balance.
    pub white_balance: [f32; 3],
    /// The robot at further instants of the exposure (motion blur): each
    /// pixel is the mean of what it shows at these and at the capture instant.
    pub blur_poses: &'a [Vec<Pose>],
    /// Background pixels in the arms' shadow, with the factor their light
    /// is multiplied by ([`crate::sim::shadow::ShadowCaster::darkened`]).
    pub shadowed: &'a [(u32, f32)],
    /// Quality of the JPEG the image passes through, 0 for none.
    pub jpeg_quality: u8,
    /// The frame's true capture instant, seconds after the session's
    /// start: where the scene's moving things are drawn.
    pub scene_secs: f64,
}

/// Rows `y0..y1` and columns `x0..x1` of an image.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Rect {
    x0: usize,
    x1: usize,
    y0: usize,
    y1: usize,
}

impl Rect {
    /// The smallest rectangle holding every robot pixel of `ids` (not the
    /// scene's, still or moving).
    fn of_robot(ids: &[u8], width: usize) -> Option<Self> {
        let robot = |id: &u8| *id != 0 && *id != MOVER_ID;
        let mut rect: Option<Self> = None;
        for (y, row) in ids.chunks_exact(width).enumerate() {
            let Some(first) = row.iter().position(robot) else {
                continue;
            };
            let last = row.iter().rposition(robot).unwrap_or(first);
            let r = rect.get_or_insert(Self {
                x0: first,
                x1: last + 1,
                y0: y,
                y1: y + 1,
            });
            r.x0 = r.x0.min(first);
            r.x1 = r.x1.max(last + 1);
            r.y1 = y + 1;
        }
        rect
    }

    fn union(self, other: Self) -> Self {
        Self {
            x0: self.x0.min(other.x0),
            x1: self.x1.max(other.x1),
            y0: self.y0.min(other.y0),
            y1: self.y1.max(other.y1),
        }
    }
}

/// The blur's further instants of one eye, drawn at half resolution.
struct HalfTarget {
    /// The eye's background depth at half resolution.
    background: Vec<f32>,
    /// A target holding only that background.
    template: Target,
    /// One target per further instant.
    targets: Vec<Target>,
    /// What of each target holds robot pixels from its last use.
    dirty: Vec<Option<Rect>>,
}

/// Working buffers of the rig's effects, made on first use.
#[derive(Default)]
struct Effects {
    /// The blur's further instants, per eye.
    blur: [Option<HalfTarget>; 2],
    /// Per pixel: the shadow's factor on the background, 1 outside a frame's use.
    shade: Vec<f32>,
    jpeg: Option<(u8, JpegLoss)>,
}
