//! Scenes with life: things that move in a scene and are not the robot.
//!
//! A scene file may declare, beside its still furniture, people walking
//! past (`[[walker]]`: an articulated figure of boxes and spheres — torso,
//! head, swinging arms and legs — walking along a line at a steady speed)
//! and objects being placed on a surface (`[[placed]]`: a box or cylinder
//! lowered from above, optionally by a forearm that then withdraws, coming
//! to rest on the surface). [`LifeSpec`] holds them as the file describes
//! them, checked; [`Life::schedule`] draws each one's timing (and a placed
//! object's place within its jitter) from the session's seed, and
//! [`Life::draw`] draws them as they are at a given instant of the session,
//! with depth, into the renderer's work target under [`MOVER_ID`]: they
//! hide the robot and the robot hides them, and their pixels are never
//! counted as the robot's.

use serde::Deserialize;

use selfsense_body::math::{Mat3, Pose, Vec3};
use selfsense_body::raster::{CamVertex, Fill, Intrinsics, Mesh, Target, draw_triangles};
use selfsense_body::rng::Rng;

/// Pixel id of a moving thing of the scene in the renderer's id plane: not
/// a part of the robot (1 to 4) nor the robot's uncounted surfaces (5).
pub const MOVER_ID: u8 = 6;

/// The most walkers a scene file may declare.
pub const MAX_WALKERS: usize = 16;
/// The most placed objects a scene file may declare.
pub const MAX_PLACED: usize = 64;
/// The latest instant a mover's `start_secs` may name, seconds.
pub const MAX_START_SECS: f64 = 3600.0;

const DEFAULT_SHIRT: [u8; 3] = [52, 84, 140];
const DEFAULT_TROUSERS: [u8; 3] = [44, 44, 52];
const DEFAULT_SKIN: [u8; 3] = [198, 150, 122];
const DEFAULT_HAIR: [u8; 3] = [50, 36, 28];

fn default_height() -> f64 {
    1.75
}
fn default_speed() -> f64 {
    1.3
}
fn default_start() -> [f64; 2] {
    [0.0, 5.0]
}
fn default_drop() -> f64 {
    0.6
}
fn default_lower() -> f64 {
    1.2
}

/// One `[[walker]]` table of a scene file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct WalkerSpec {
    from: [f64; 2],
    to: [f64; 2],
    floor_z: f64,
    #[serde(default = "default_height")]
    height: f64,
    #[serde(default = "default_speed")]
    speed: f64,
    #[serde(default = "default_start")]
    start_secs: [f64; 2],
    every_secs: Option<f64>,
    shirt: Option<[u8; 3]>,
    trousers: Option<[u8; 3]>,
    skin: Option<[u8; 3]>,
    hair: Option<[u8; 3]>,
}

/// One `[[placed]]` table of a scene file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct PlacedSpec {
    kind: String,
    size: Option<[f64; 3]>,
    radius: Option<f64>,
    height: Option<f64>,
    at: [f64; 2],
    #[serde(default)]
    jitter: [f64; 2],
    surface_z: f64,
    #[serde(default)]
    yaw: f64,
    #[serde(default = "default_drop")]
    drop_m: f64,
    #[serde(default = "default_lower")]
    lower_secs: f64,
    #[serde(default = "default_start")]
    start_secs: [f64; 2],
    color: [u8; 3],
    hand: Option<[u8; 3]>,
}

/// The moving things a scene file declares, checked when the file is read.
#[derive(Debug, Clone, Default)]
pub struct LifeSpec {
    walkers: Vec<WalkerSpec>,
    placed: Vec<PlacedSpec>,
}

fn in_range(key: &str, value: f64, lo: f64, hi: f64, unit: &str) -> Result<(), String> {
    if value.is_finite() && (lo..=hi).contains(&value) {
        Ok(())
    } else {
        Err(format!(
            "{key} = {value} is out of range: use {lo} to {hi} {unit}"
        ))
    }
}

fn check_start(start: [f64; 2]) -> Result<(), String> {
    let [a, b] = start;
    if a.is_finite() && b.is_finite() && 0.0 <= a && a <= b && b <= MAX_START_SECS {
        Ok(())
    } else {
        Err(format!(
            "start_secs = {start:?} is not a range [earliest, latest] of seconds after the session's start within 0 to {MAX_START_SECS}"
        ))
    }
}

fn check_point(key: &str, p: [f64; 2]) -> Result<(), String> {
    if p.iter().all(|v| v.is_finite() && v.abs() <= 100.0) {
        Ok(())
    } else {
        Err(format!(
            "{key} = {p:?} is not a place on the floor plan: use metres within ±100"
        ))
    }
}

impl LifeSpec {
    pub(crate) fn new(walkers: Vec<WalkerSpec>, placed: Vec<PlacedSpec>) -> Self {
        Self { walkers, placed }
    }

    /// Whether the scene declares nothing that moves.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.walkers.is_empty() && self.placed.is_empty()
    }

    /// Checks every value against its range; the error names the table,
    /// its number (from 0, in file order) and the key.
    ///
    /// # Errors
    /// A value out of range, too many tables, or a bad geometry.
    pub(crate) fn check(walkers: &[WalkerSpec], placed: &[PlacedSpec]) -> Result<(), String> {
        if walkers.len() > MAX_WALKERS {
            return Err(format!("more than {MAX_WALKERS} [[walker]] tables"));
        }
        if placed.len() > MAX_PLACED {
            return Err(format!("more than {MAX_PLACED} [[placed]] tables"));
        }
        for (i, w) in walkers.iter().enumerate() {
            let at = |problem: String| format!("[[walker]] {i}: {problem}");
            check_point("from", w.from).map_err(at)?;
            check_point("to", w.to).map_err(at)?;
            let length = (w.to[0] - w.from[0]).hypot(w.to[1] - w.from[1]);
            if length < 0.1 {
                return Err(at("from and to are less than 0.1 m apart".to_owned()));
            }
            in_range("floor_z", w.floor_z, -10.0, 10.0, "m").map_err(at)?;
            in_range("height", w.height, 0.5, 2.5, "m").map_err(at)?;
            in_range("speed", w.speed, 0.2, 3.0, "m/s").map_err(at)?;
            check_start(w.start_secs).map_err(at)?;
            if let Some(every) = w.every_secs {
                let walk = length / w.speed;
                in_range(
                    "every_secs",
                    every,
                    walk,
                    MAX_START_SECS,
                    "s (no shorter than the walk from `from` to `to` takes)",
                )
                .map_err(at)?;
            }
        }
        for (i, p) in placed.iter().enumerate() {
            let at = |problem: String| format!("[[placed]] {i}: {problem}");
            let size_ok = |v: f64| v.is_finite() && (0.005..=2.0).contains(&v);
            match (p.kind.as_str(), p.size, p.radius, p.height) {
                ("box", Some(size), _, _) if size.iter().all(|&v| size_ok(v)) => {}
                ("cylinder", _, Some(r), Some(h)) if size_ok(r) && size_ok(h) => {}
                _ => {
                    return Err(at(format!(
                        "kind = {:?} with bad geometry: a \"box\" needs size = [x, y, z], a \"cylinder\" radius and height, all 0.005 to 2 m",
                        p.kind
                    )));
                }
            }
            check_point("at", p.at).map_err(at)?;
            for (axis, j) in ["x", "y"].iter().zip(p.jitter) {
                in_range(&format!("jitter's {axis}"), j, 0.0, 10.0, "m").map_err(at)?;
            }
            in_range("surface_z", p.surface_z, -10.0, 10.0, "m").map_err(at)?;
            in_range("yaw", p.yaw, -10.0, 10.0, "rad").map_err(at)?;
            in_range("drop_m", p.drop_m, 0.0, 3.0, "m").map_err(at)?;
            in_range("lower_secs", p.lower_secs, 0.1, 10.0, "s").map_err(at)?;
            check_start(p.start_secs).map_err(at)?;
        }
        Ok(())
    }
}

/// The scene's light, as the moving things are shaded by it.
#[derive(Debug, Clone, Copy)]
pub struct MoverLight {
    /// Ambient light factor.
    pub ambient: f64,
    /// Key light strength.
    pub key_intensity: f64,
    /// Unit direction towards the key light, base frame.
    pub key_light: Vec3,
}

/// One solid piece of a mover: a mesh in its own frame and its colour.
#[derive(Debug, Clone)]
struct Piece {
    mesh: Mesh,
    color: [f32; 3],
}

/// A walker scheduled for a session.
#[derive(Debug, Clone)]
struct Walker {
    from: Vec3,
    /// Unit direction of the walk, horizontal.
    direction: Vec3,
    length_m: f64,
    speed: f64,
    height: f64,
    start_secs: f64,
    every_secs: Option<f64>,
    /// The gait's phase at the start of each walk, radians.
    phase: f64,
    torso: Piece,
    head: Piece,
    hair: Piece,
    arm: Piece,
    hand: Piece,
    leg: Piece,
    foot: Piece,
}

/// A placed object scheduled for a session.
#[derive(Debug, Clone)]
struct Placed {
    /// Where its bottom's centre comes to rest.
    rest: Vec3,
    rotation: Mat3,
    /// Half its height: from its centre to its bottom.
    half_height: f64,
    drop_m: f64,
    lower_secs: f64,
    start_secs: f64,
    piece: Piece,
    hand: Option<Piece>,
}

/// Forearm of a placing hand: length, m.
const FOREARM_M: f64 = 0.42;

/// A scene's moving things, scheduled for one session: each one's start
/// (and a placed object's place) drawn from the session's seed.
#[derive(Debug, Clone)]
pub struct Life {
    walkers: Vec<Walker>,
    placed: Vec<Placed>,
    light: MoverLight,
}

fn rgb(c: [u8; 3]) -> [f32; 3] {
    c.map(f32::from)
}

/// Minimum jerk from 0 to 1 over `s` in 0 to 1.
fn smooth(s: f64) -> f64 {
    let s = s.clamp(0.0, 1.0);
    s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)
}

/// Amplitude of a walker's leg swing, radians.
const LEG_SWING_RAD: f64 = 0.42;

impl Life {
    /// Schedules `spec`'s moving things for a session with `seed`, shaded
    /// by `light`.
    #[must_use]
    pub fn schedule(spec: &LifeSpec, light: MoverLight, seed: u64) -> Self {
        let mut rng = Rng::new(seed, 0x11_FE);
        let walkers = spec
            .walkers
            .iter()
            .map(|w| {
                let from = Vec3::new(w.from[0], w.from[1], w.floor_z);
                let delta = Vec3::new(w.to[0] - w.from[0], w.to[1] - w.from[1], 0.0);
                let h = w.height;
                let skin = rgb(w.skin.unwrap_or(DEFAULT_SKIN));
                let shirt = rgb(w.shirt.unwrap_or(DEFAULT_SHIRT));
                let trousers = rgb(w.trousers.unwrap_or(DEFAULT_TROUSERS));
                Walker {
                    from,
                    direction: delta.normalized(),
                    length_m: delta.length(),
                    speed: w.speed,
                    height: h,
                    start_secs: rng.range(w.start_secs[0], w.start_secs[1]),
                    every_secs: w.every_secs,
                    phase: rng.range(0.0, std::f64::consts::TAU),
                    torso: Piece {
                        mesh: Mesh::cuboid([0.12 * h, 0.24 * h, 0.32 * h]),
                        color: shirt,
                    },
                    head: Piece {
                        mesh: Mesh::sphere(0.066 * h, 14, 8),
                        color: skin,
                    },
                    hair: Piece {
                        mesh: Mesh::sphere(0.068 * h, 14, 8),
                        color: rgb(w.hair.unwrap_or(DEFAULT_HAIR)),
                    },
                    arm: Piece {
                        mesh: Mesh::cuboid([0.065 * h, 0.06 * h, 0.32 * h]),
                        color: shirt,
                    },
                    hand: Piece {
                        mesh: Mesh::cuboid([0.05 * h, 0.035 * h, 0.08 * h]),
                        color: skin,
                    },
                    leg: Piece {
                        mesh: Mesh::cuboid([0.09 * h, 0.085 * h, 0.48 * h]),
                        color: trousers,
                    },
                    foot: Piece {
                        mesh: Mesh::cuboid([0.15 * h, 0.06 * h, 0.035 * h]),
                        color: [40.0, 36.0, 34.0],
                    },
                }
            })
            .collect();
        let placed = spec
            .placed
            .iter()
            .map(|p| {
                let (mesh, height) = match (p.kind.as_str(), p.size, p.radius, p.height) {
                    ("box", Some(size), _, _) => (Mesh::cuboid(size), size[2]),
                    (_, _, Some(r), Some(h)) => (Mesh::cylinder(r, h, 20), h),
                    // Checked when the file was read; a cube stands in.
                    _ => (Mesh::cuboid([0.05; 3]), 0.05),
                };
                let start_secs = rng.range(p.start_secs[0], p.start_secs[1]);
                let jitter = [
                    rng.range(-1.0, 1.0) * p.jitter[0],
                    rng.range(-1.0, 1.0) * p.jitter[1],
                ];
                let yaw = p.yaw + rng.range(-0.2, 0.2);
                Placed {
                    rest: Vec3::new(p.at[0] + jitter[0], p.at[1] + jitter[1], p.surface_z),
                    rotation: Mat3::from_rpy(0.0, 0.0, yaw),
                    half_height: height / 2.0,
                    drop_m: p.drop_m,
                    lower_secs: p.lower_secs,
                    start_secs,
                    piece: Piece {
                        mesh,
                        color: rgb(p.color),
                    },
                    hand: p.hand.map(|c| Piece {
                        mesh: Mesh::cuboid([0.07, 0.07, FOREARM_M]),
                        color: rgb(c),
                    }),
                }
            })
            .collect();
        Self {
            walkers,
            placed,
            light,
        }
    }

    /// Whether nothing moves.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.walkers.is_empty() && self.placed.is_empty()
    }

    /// Where walker `index` stands `t_secs` after the session's start (the
    /// point on the floor under its hips, base frame), or `None` while it
    /// is not walking (before its start, between walks, after its walk).
    #[must_use]
    pub fn walker_position(&self, index: usize, t_secs: f64) -> Option<Vec3> {
        let w = self.walkers.get(index)?;
        w.distance(t_secs).map(|d| w.from + w.direction * d)
    }

    /// The pose (`base_from_object`, its centre) of placed object `index`
    /// `t_secs` after the session's start, or `None` before it appears.
    #[must_use]
    pub fn placed_pose(&self, index: usize, t_secs: f64) -> Option<Pose> {
        self.placed.get(index)?.pose(t_secs)
    }

    /// The instant placed object `index` comes to rest, seconds after the
    /// session's start.
    #[must_use]
    pub fn placed_at_rest_secs(&self, index: usize) -> Option<f64> {
        self.placed.get(index).map(|p| p.start_secs + p.lower_secs)
    }

    /// Draws every moving thing as it is `t_secs` after the session's start
    /// into `target` (depth-tested, writing depth and [`MOVER_ID`]).
    pub fn draw(&self, target: &mut Target, k: &Intrinsics, camera_from_base: &Pose, t_secs: f64) {
        let mut scratch = Vec::new();
        let mut draw = |piece: &Piece, base_from_piece: Pose| {
            self.draw_piece(
                target,
                k,
                camera_from_base,
                piece,
                base_from_piece,
                &mut scratch,
            );
        };
        for w in &self.walkers {
            let Some(d) = w.distance(t_secs) else {
                continue;
            };
            let h = w.height;
            let swing = LEG_SWING_RAD * (w.phase + d * std::f64::consts::TAU / w.stride_m()).sin();
            // The hips drop as the legs spread, keeping the lower foot down.
            let bob = 0.5 * h * (1.0 - swing.cos());
            let yaw = w.direction.y.atan2(w.direction.x);
            let facing = Mat3::from_rpy(0.0, 0.0, yaw);
            let origin = w.from + w.direction * d - Vec3::new(0.0, 0.0, bob);
            let at = |local: Vec3| origin + facing * local;
            let upright = |local: Vec3| Pose {
                rotation: facing,
                translation: at(local),
            };
            draw(&w.torso, upright(Vec3::new(0.0, 0.0, 0.66 * h)));
            draw(&w.hair, upright(Vec3::new(-0.008 * h, 0.0, 0.912 * h)));
            draw(&w.head, upright(Vec3::new(0.006 * h, 0.0, 0.9 * h)));
            for side in [1.0, -1.0] {
                // Each leg swings about its hip, the arm on its side the
                // other way about its shoulder.
                let leg_angle = side * swing;
                let leg = facing * Mat3::from_rpy(0.0, leg_angle, 0.0);
                let hip = at(Vec3::new(0.0, side * 0.055 * h, 0.5 * h));
                let limb = |rotation: Mat3, top: Vec3, local: Vec3| Pose {
                    rotation,
                    translation: top + rotation * local,
                };
                draw(&w.leg, limb(leg, hip, Vec3::new(0.0, 0.0, -0.24 * h)));
                draw(
                    &w.foot,
                    limb(leg, hip, Vec3::new(0.035 * h, 0.0, -0.4825 * h)),
                );
                let arm = facing * Mat3::from_rpy(0.0, -0.8 * leg_angle, 0.0);
                let shoulder = at(Vec3::new(0.0, side * 0.155 * h, 0.8 * h));
                draw(&w.arm, limb(arm, shoulder, Vec3::new(0.0, 0.0, -0.16 * h)));
                draw(&w.hand, limb(arm, shoulder, Vec3::new(0.0, 0.0, -0.36 * h)));
            }
        }
        for p in &self.placed {
            let Some(pose) = p.pose(t_secs) else {
                continue;
            };
            draw(&p.piece, pose);
            if let (Some(hand), Some(top)) = (&p.hand, p.hand_top(t_secs)) {
                draw(
                    hand,
                    Pose {
                        rotation: p.rotation,
                        translation: top + Vec3::new(0.0, 0.0, FOREARM_M / 2.0),
                    },
                );
            }
        }
    }

    fn draw_piece(
        &self,
        target: &mut Target,
        k: &Intrinsics,
        camera_from_base: &Pose,
        piece: &Piece,
        base_from_piece: Pose,
        triangles: &mut Vec<[CamVertex; 3]>,
    ) {
        let camera_from_piece = *camera_from_base * base_from_piece;
        let light = &self.light;
        let vertex = |i: u32| {
            let i = i as usize;
            let normal = base_from_piece.transform_vector(piece.mesh.normals[i]);
            let lit =
                (light.ambient + light.key_intensity * normal.dot(light.key_light).max(0.0)) as f32;
            CamVertex {
                p: camera_from_piece.transform_point(piece.mesh.positions[i]),
                color: piece.color.map(|c| c * lit),
                uv: [0.0, 0.0],
            }
        };
        triangles.clear();
        triangles.extend(piece.mesh.triangles.iter().map(|t| t.map(vertex)));
        draw_triangles(target, k, triangles, &Fill::Shaded { id: MOVER_ID });
    }
}

impl Walker {
    /// Two steps: the distance over which the gait repeats.
    fn stride_m(&self) -> f64 {
        4.0 * 0.5 * self.height * LEG_SWING_RAD.sin()
    }

    /// How far along its line the walker is at `t_secs`, if walking.
    fn distance(&self, t_secs: f64) -> Option<f64> {
        let mut since = t_secs - self.start_secs;
        if since < 0.0 {
            return None;
        }
        if let Some(every) = self.every_secs {
            since = since.rem_euclid(every);
        }
        let d = since * self.speed;
        (d <= self.length_m).then_some(d)
    }
}

impl Placed {
    /// How far through its lowering the object is at `t_secs`, 0 to 1.
    fn progress(&self, t_secs: f64) -> Option<f64> {
        let since = t_secs - self.start_secs;
        (since >= 0.0).then(|| smooth(since / self.lower_secs))
    }

    fn pose(&self, t_secs: f64) -> Option<Pose> {
        let s = self.progress(t_secs)?;
        let lift = self.drop_m * (1.0 - s);
        Some(Pose {
            rotation: self.rotation,
            translation: self.rest + Vec3::new(0.0, 0.0, self.half_height + lift),
        })
    }

    /// Where the placing forearm's lower end is: on the object's top while
    /// it is lowered, then withdrawing upwards by `drop_m` plus a forearm's
    /// length over `lower_secs`; `None` once withdrawn.
    fn hand_top(&self, t_secs: f64) -> Option<Vec3> {
        let since = t_secs - self.start_secs;
        let top = self.pose(t_secs)?.translation + Vec3::new(0.0, 0.0, self.half_height);
        if since <= self.lower_secs {
            return Some(top);
        }
        let back = (since - self.lower_secs) / self.lower_secs;
        (back < 1.0).then(|| top + Vec3::new(0.0, 0.0, (self.drop_m + FOREARM_M) * smooth(back)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn minimum_jerk_runs_from_rest_to_rest() {
        assert!(smooth(0.0).abs() < 1e-12);
        assert!((smooth(1.0) - 1.0).abs() < 1e-12);
        assert!((smooth(0.5) - 0.5).abs() < 1e-12);
        assert!((smooth(2.0) - 1.0).abs() < 1e-12);
    }
}
