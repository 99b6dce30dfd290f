//! The arms' shadows on the table and objects, cast by the scene's key
//! light. The scene is static, so where each background pixel lies in the
//! light's view, and how much of its light is the key light's, is worked
//! out once per session; each frame then renders the robot alone into a
//! small shadow map seen from the light and darkens the background pixels
//! it covers. Only pixels in the map's tiles that hold some of the robot
//! are looked at, so a frame costs about what its shadow covers.
//!
//! The key light is a direction, so the light's view is a distant
//! perspective camera along it, nearly orthographic. Surfaces count as
//! diffuse (an emissive screen is darkened as a lit one would be); the
//! robot does not shadow itself.

use selfsense_body::math::{Mat3, Pose, Vec3};
use selfsense_body::raster::{Intrinsics, Target};

/// Shadow-map side, texels.
const MAP_SIZE: usize = 512;
/// Tile side, texels: the unit in which covered parts of the map are found.
const TILE: usize = 8;
/// How far the light's camera stands from the scene, metres.
const LIGHT_DISTANCE_M: f64 = 25.0;
/// Receivers this far from the robot's base at most, metres: no arm reaches
/// further, so nothing there is shadowed.
const REACH_M: f64 = 2.6;
/// A point is in shadow only if the robot is this much nearer the light, metres.
const BIAS_M: f32 = 0.015;
/// Pixels where the key light gives less than this share of the light are left alone.
const LEAST_SHARE: f32 = 0.02;

/// One background pixel that a shadow may fall on.
#[derive(Debug, Clone, Copy)]
struct Receiver {
    /// Pixel index in its eye's image.
    pixel: u32,
    /// Its point in the shadow map, texels.
    u: f32,
    v: f32,
    /// The inverse depth, in the light's view, beyond which the robot is
    /// nearer the light than it by more than the bias.
    inv_limit: f32,
    /// The key light's share of its light.
    share: f32,
}

/// What one eye's background offers to shadows, in tile order.
#[derive(Debug, Clone, Default)]
struct Receivers {
    /// `tiles × tiles + 1` offsets into `all`.
    tile_start: Vec<u32>,
    all: Vec<Receiver>,
}

/// A background as [`ShadowCaster::new`] takes it: one eye's view of the scene.
pub struct Background<'a> {
    /// Where the eye is.
    pub base_from_eye: Pose,
    /// Its intrinsics.
    pub intrinsics: Intrinsics,
    /// Image width, pixels.
    pub width: usize,
    /// Inverse depth of every pixel (0 where the eye sees nothing).
    pub inv_depth: &'a [f32],
}

/// The key light's shadows for one session: the receivers of both eyes,
/// and the shadow map of the current frame.
pub struct ShadowCaster {
    light_from_base: Pose,
    intrinsics: Intrinsics,
    map: Target,
    /// Tiles whose receivers sample some of the robot.
    covered: Vec<bool>,
    eyes: Vec<Receivers>,
    strength: f32,
}

impl ShadowCaster {
    /// Prepares the receivers of each eye's background for a key light
    /// towards `key_light` (unit, base frame) with `ambient` and
    /// `key_intensity`; `strength` is the share of the key light the arms block.
    #[must_use]
    pub fn new(
        backgrounds: &[Background<'_>],
        key_light: Vec3,
        ambient: f64,
        key_intensity: f64,
        strength: f64,
    ) -> Self {
        let key = key_light.normalized();
        // The light's camera: looking along the light, centred on what the
        // eyes see within the arms' reach.
        let near = |p: &Vec3| Vec3::new(p.x, p.y, 0.0).length() < REACH_M;
        let first = backgrounds.first().map(points_in_base).unwrap_or_default();
        let (sum, n) = first
            .iter()
            .flatten()
            .filter(|p| near(p))
            .fold((Vec3::default(), 0usize), |(s, n), p| (s + *p, n + 1));
        drop(first);
        let centre = if n > 0 {
            sum * (1.0 / n as f64)
        } else {
            Vec3::new(0.8, 0.0, 0.0)
        };
        let forward = -key;
        let helper = if forward.z.abs() < 0.9 {
            Vec3::new(0.0, 0.0, 1.0)
        } else {
            Vec3::new(1.0, 0.0, 0.0)
        };
        let right = forward.cross(helper).normalized();
        let down = forward.cross(right);
        let base_from_light = Pose {
            rotation: Mat3::from_columns(right, down, forward),
            translation: centre + key * LIGHT_DISTANCE_M,
        };
        let light_from_base = base_from_light.inverse();
        let focal = (MAP_SIZE as f64 / 2.0) / (REACH_M / LIGHT_DISTANCE_M);
        let intrinsics = Intrinsics {
            fx: focal,
            fy: focal,
            cx: MAP_SIZE as f64 / 2.0,
            cy: MAP_SIZE as f64 / 2.0,
        };
        let tiles = MAP_SIZE / TILE;
        let eyes = backgrounds
            .iter()
            .map(|bg| {
                let points = points_in_base(bg);
                let points = &points;
                let eye_position = bg.base_from_eye.translation;
                let mut all = Vec::new();
                for (i, p) in points.iter().enumerate() {
                    let Some(p) = *p else { continue };
                    if !near(&p) {
                        continue;
                    }
                    let Some(normal) = normal_at(points, i, bg.width) else {
                        continue;
                    };
                    let normal = if normal.dot(eye_position - p) < 0.0 {
                        -normal
                    } else {
                        normal
                    };
                    let lit = key_intensity * normal.dot(key).max(0.0);
                    let share = (lit / (ambient + lit).max(1e-6)) as f32;
                    if share < LEAST_SHARE {
                        continue;
                    }
                    let q = light_from_base.transform_point(p);
                    let u = intrinsics.fx * q.x / q.z + intrinsics.cx;
                    let v = intrinsics.fy * q.y / q.z + intrinsics.cy;
                    let inside = |c: f64| c >= 1.0 && c < (MAP_SIZE - 1) as f64;
                    if !(inside(u) && inside(v)) {
                        continue;
                    }
                    all.push(Receiver {
                        pixel: i as u32,
                        u: u as f32,
                        v: v as f32,
                        inv_limit: (1.0 / (q.z - f64::from(BIAS_M))) as f32,
                        share,
                    });
                }
                let tile_of = |r: &Receiver| (r.v as usize / TILE) * tiles + r.u as usize / TILE;
                all.sort_by_key(|r| (tile_of(r), r.pixel));
                let mut tile_start = vec![0u32; tiles * tiles + 1];
                for r in &all {
                    tile_start[tile_of(r) + 1] += 1;
                }
                for t in 1..tile_start.len() {
                    tile_start[t] += tile_start[t - 1];
                }
                Receivers { tile_start, all }
            })
            .collect();
        Self {
            light_from_base,
            intrinsics,
            map: Target::new(MAP_SIZE, MAP_SIZE),
            covered: vec![false; tiles * tiles],
            eyes,
            strength: strength as f32,
        }
    }

    /// Renders this frame's shadow map: `draw` draws the robot's ids and
    /// depth into the target given, through the intrinsics given, from the
    /// pose given (`camera_from_base` of the light's camera).
    pub fn cast(&mut self, draw: impl FnOnce(&mut Target, &Intrinsics, &Pose)) {
        self.map.inv_depth.fill(0.0);
        self.map.ids.fill(0);
        draw(&mut self.map, &self.intrinsics, &self.light_from_base);
        // A receiver in a tile samples the texels from one before the
        // tile to its last: a robot texel matters to its own tile and to
        // the tile after it, in either direction.
        let tiles = MAP_SIZE / TILE;
        self.covered.fill(false);
        for (y, row) in self.map.ids.chunks_exact(MAP_SIZE).enumerate() {
            let Some(first) = row.iter().position(|&id| id != 0) else {
                continue;
            };
            let last = row.iter().rposition(|&id| id != 0).unwrap_or(first);
            for ty in [y / TILE, ((y + 1) / TILE).min(tiles - 1)] {
                for (x, _) in row[first..=last]
                    .iter()
                    .enumerate()
                    .filter(|(_, id)| **id != 0)
                {
                    let x = first + x;
                    self.covered[ty * tiles + x / TILE] = true;
                    self.covered[ty * tiles + ((x + 1) / TILE).min(tiles - 1)] = true;
                }
            }
        }
    }

    /// The pixels of eye `eye` (0 left, 1 right) this frame's shadow darkens,
    /// with the factor their light is multiplied by, into `out` (cleared first).
    pub fn darkened(&self, eye: usize, out: &mut Vec<(u32, f32)>) {
        out.clear();
        let Some(receivers) = self.eyes.get(eye) else {
            return;
        };
        let depth = &self.map.inv_depth;
        for (t, covered) in self.covered.iter().enumerate() {
            if !covered {
                continue;
            }
            let range = receivers.tile_start[t] as usize..receivers.tile_start[t + 1] as usize;
            for r in &receivers.all[range] {
                // Bilinear percentage-closer filtering over the four
                // nearest texels: a soft edge one texel wide. Texels
                // without the robot hold 0, beyond no limit.
                let (fx, fy) = (r.u - 0.5, r.v - 0.5);
                let (x0, y0) = (fx as usize, fy as usize);
                let (ax, ay) = (fx - x0 as f32, fy - y0 as f32);
                let i = y0 * MAP_SIZE + x0;
                let hit = |j: usize| if depth[j] > r.inv_limit { 1.0 } else { 0.0 };
                let shade = (1.0 - ay) * ((1.0 - ax) * hit(i) + ax * hit(i + 1))
                    + ay * ((1.0 - ax) * hit(i + MAP_SIZE) + ax * hit(i + MAP_SIZE + 1));
                if shade > 0.0 {
                    out.push((r.pixel, 1.0 - self.strength * shade * r.share));
                }
            }
        }
    }
}

/// Each pixel's point in the base frame, where the eye sees something.
fn points_in_base(bg: &Background<'_>) -> Vec<Option<Vec3>> {
    let k = &bg.intrinsics;
    bg.inv_depth
        .iter()
        .enumerate()
        .map(|(i, &inv)| {
            (inv > 0.0).then(|| {
                let z = 1.0 / f64::from(inv);
                let (px, py) = ((i % bg.width) as f64 + 0.5, (i / bg.width) as f64 + 0.5);
                let p = Vec3::new((px - k.cx) / k.fx * z, (py - k.cy) / k.fy * z, z);
                bg.base_from_eye.transform_point(p)
            })
        })
        .collect()
}

/// The surface normal at pixel `i` from its neighbours' points (unoriented),
/// where they lie on the same surface.
fn normal_at(points: &[Option<Vec3>], i: usize, width: usize) -> Option<Vec3> {
    let p = points[i]?;
    let (x, y) = (i % width, i / width);
    let near = |q: Vec3| (q - p).length() < 0.05;
    let neighbour = |j: Option<usize>| {
        j.and_then(|j| points.get(j).copied().flatten())
            .filter(|q| near(*q))
    };
    let across = neighbour((x + 1 < width).then_some(i + 1))
        .map(|q| q - p)
        .or_else(|| neighbour(x.checked_sub(1).map(|_| i - 1)).map(|q| p - q))?;
    let along = neighbour(Some(i + width))
        .map(|q| q - p)
        .or_else(|| neighbour(y.checked_sub(1).map(|_| i - width)).map(|q| p - q))?;
    let n = across.cross(along);
    (n.length() > 1e-12).then(|| n.normalized())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_box_over_a_floor_shadows_the_floor_below_it_only() {
        // An eye 2 m above a floor at z = 0, looking straight down; the
        // light straight above; a "robot" is a square 40 cm on a side at
        // 1 m, drawn into the map by hand.
        let (w, h) = (64usize, 64usize);
        let k = Intrinsics {
            fx: 40.0,
            fy: 40.0,
            cx: 32.0,
            cy: 32.0,
        };
        let base_from_eye = Pose {
            rotation: Mat3::from_columns(
                Vec3::new(0.0, -1.0, 0.0),
                Vec3::new(-1.0, 0.0, 0.0),
                Vec3::new(0.0, 0.0, -1.0),
            ),
            translation: Vec3::new(0.5, 0.0, 2.0),
        };
        let inv_depth = vec![0.5f32; w * h];
        let bg = Background {
            base_from_eye,
            intrinsics: k,
            width: w,
            inv_depth: &inv_depth,
        };
        let mut caster = ShadowCaster::new(&[bg], Vec3::new(0.0, 0.0, 1.0), 0.4, 0.8, 1.0);
        caster.cast(|target, k, light_from_base| {
            // The square, by projecting its corners' span.
            let to_map = |b: Vec3| {
                let q = light_from_base.transform_point(b);
                (k.fx * q.x / q.z + k.cx, k.fy * q.y / q.z + k.cy, q.z)
            };
            let (u0, v0, z) = to_map(Vec3::new(0.3, -0.2, 1.0));
            let (u1, v1, _) = to_map(Vec3::new(0.7, 0.2, 1.0));
            for y in v0.min(v1) as usize..v0.max(v1) as usize {
                for x in u0.min(u1) as usize..u0.max(u1) as usize {
                    target.ids[y * target.width + x] = 1;
                    target.inv_depth[y * target.width + x] = (1.0 / z) as f32;
                }
            }
        });
        let mut out = Vec::new();
        caster.darkened(0, &mut out);
        assert!(!out.is_empty());
        // Under the light from above, a floor point is shadowed exactly
        // when it lies below the square.
        let lit_share = 0.8 / 1.2;
        for &(pixel, factor) in &out {
            let (x, y) = (pixel as usize % w, pixel as usize / w);
            let p = base_from_eye.transform_point(Vec3::new(
                (x as f64 + 0.5 - 32.0) / 40.0 * 2.0,
                (y as f64 + 0.5 - 32.0) / 40.0 * 2.0,
                2.0,
            ));
            assert!(p.x > 0.28 && p.x < 0.72 && p.y.abs() < 0.22, "{p:?}");
            assert!(
                factor >= 1.0 - lit_share as f32 - 1e-4 && factor < 1.0,
                "{factor}"
            );
        }
        let inside = out
            .iter()
            .filter(|(_, f)| (*f - (1.0 - lit_share as f32)).abs() < 1e-4)
            .count();
        // The square's footprint is 8 × 8 pixels of this eye.
        assert!((49..=81).contains(&inside), "{inside}");
    }
}
