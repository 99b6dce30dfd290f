//! A CPU triangle rasteriser: depth-buffered, Gouraud-shaded solids for the
//! robot, and per-pixel procedural materials for the static scene.
//!
//! Coordinates are a camera's optical frame (x right, y down, z forward);
//! depth is stored as `1/z` (larger is nearer), interpolated linearly in
//! screen space, which is exact for a pinhole camera.

use crate::math::Vec3;

/// Nearest distance drawn, metres.
pub const NEAR_M: f64 = 0.05;

/// Pinhole intrinsics of the target image.
#[derive(Debug, Clone, Copy)]
pub struct Intrinsics {
    /// Focal length x, pixels.
    pub fx: f64,
    /// Focal length y, pixels.
    pub fy: f64,
    /// Principal point x.
    pub cx: f64,
    /// Principal point y.
    pub cy: f64,
}

/// Colour, depth and part-id planes of one image.
#[derive(Debug, Clone)]
pub struct Target {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Linear colour in 0..255, RGB.
    pub color: Vec<[f32; 3]>,
    /// `1/z` of the nearest surface so far (0 = nothing).
    pub inv_depth: Vec<f32>,
    /// Part id of the nearest surface (0 = scene).
    pub ids: Vec<u8>,
}

impl Target {
    /// An empty target: black, infinitely far, no parts.
    #[must_use]
    pub fn new(width: usize, height: usize) -> Self {
        let n = width * height;
        Self {
            width,
            height,
            color: vec![[0.0; 3]; n],
            inv_depth: vec![0.0; n],
            ids: vec![0; n],
        }
    }
}

/// A triangle mesh with per-vertex normals and face-local texture coordinates.
#[derive(Debug, Clone, Default)]
pub struct Mesh {
    /// Vertex positions.
    pub positions: Vec<Vec3>,
    /// Vertex normals (unit).
    pub normals: Vec<Vec3>,
    /// Face-local coordinates in metres, for procedural materials.
    pub uvs: Vec<[f64; 2]>,
    /// Triangles, counter-clockwise seen from outside.
    pub triangles: Vec<[u32; 3]>,
}

impl Mesh {
    fn push(&mut self, p: Vec3, n: Vec3, uv: [f64; 2]) -> u32 {
        self.positions.push(p);
        self.normals.push(n);
        self.uvs.push(uv);
        (self.positions.len() - 1) as u32
    }

    /// A cylinder along z, centred on the origin, with `segments` sides and caps.
    #[must_use]
    pub fn cylinder(radius: f64, length: f64, segments: usize) -> Self {
        let mut m = Self::default();
        let h = length / 2.0;
        let ring = |i: usize| {
            let a = std::f64::consts::TAU * i as f64 / segments as f64;
            (a.cos(), a.sin(), a)
        };
        for i in 0..segments {
            let (c0, s0, a0) = ring(i);
            let (c1, s1, a1) = ring(i + 1);
            let n0 = Vec3::new(c0, s0, 0.0);
            let n1 = Vec3::new(c1, s1, 0.0);
            let v00 = m.push(
                Vec3::new(radius * c0, radius * s0, -h),
                n0,
                [a0 * radius, -h],
            );
            let v10 = m.push(
                Vec3::new(radius * c1, radius * s1, -h),
                n1,
                [a1 * radius, -h],
            );
            let v11 = m.push(Vec3::new(radius * c1, radius * s1, h), n1, [a1 * radius, h]);
            let v01 = m.push(Vec3::new(radius * c0, radius * s0, h), n0, [a0 * radius, h]);
            m.triangles.push([v00, v10, v11]);
            m.triangles.push([v00, v11, v01]);
            for (z, n) in [(h, 1.0), (-h, -1.0)] {
                let normal = Vec3::new(0.0, 0.0, n);
                let centre = m.push(Vec3::new(0.0, 0.0, z), normal, [0.0, 0.0]);
                let a = m.push(
                    Vec3::new(radius * c0, radius * s0, z),
                    normal,
                    [radius * c0, radius * s0],
                );
                let b = m.push(
                    Vec3::new(radius * c1, radius * s1, z),
                    normal,
                    [radius * c1, radius * s1],
                );
                m.triangles.push(if n > 0.0 {
                    [centre, a, b]
                } else {
                    [centre, b, a]
                });
            }
        }
        m
    }

    /// A sphere centred on the origin: `rings` bands of latitude, each of
    /// `segments` quads (the poles' as triangles).
    #[must_use]
    pub fn sphere(radius: f64, segments: usize, rings: usize) -> Self {
        let mut m = Self::default();
        let (segments, rings) = (segments.max(3), rings.max(2));
        let point = |ring: usize, segment: usize| {
            let polar = std::f64::consts::PI * ring as f64 / rings as f64;
            let azimuth = std::f64::consts::TAU * segment as f64 / segments as f64;
            let n = Vec3::new(
                polar.sin() * azimuth.cos(),
                polar.sin() * azimuth.sin(),
                polar.cos(),
            );
            (n * radius, n, [azimuth * radius, polar * radius])
        };
        for ring in 0..rings {
            for segment in 0..segments {
                let corners = [
                    point(ring, segment),
                    point(ring + 1, segment),
                    point(ring + 1, segment + 1),
                    point(ring, segment + 1),
                ];
                let [a, b, c, d] = corners.map(|(p, n, uv)| m.push(p, n, uv));
                // Counter-clockwise seen from outside; the poles' quads are
                // triangles with one side of zero length.
                if ring + 1 < rings {
                    m.triangles.push([a, b, c]);
                }
                if ring > 0 {
                    m.triangles.push([a, c, d]);
                }
            }
        }
        m
    }

    /// A box centred on the origin with edge lengths `size`.
    #[must_use]
    pub fn cuboid(size: [f64; 3]) -> Self {
        let mut m = Self::default();
        let half = [size[0] / 2.0, size[1] / 2.0, size[2] / 2.0];
        // For each face: normal axis, sign; the two in-face axes (u, v) with u × v = normal.
        for (axis, u_axis, v_axis) in [(0, 1, 2), (1, 2, 0), (2, 0, 1)] {
            for sign in [1.0, -1.0] {
                let corner = |su: f64, sv: f64| {
                    let mut p = [0.0; 3];
                    p[axis] = sign * half[axis];
                    p[u_axis] = su * half[u_axis];
                    p[v_axis] = sv * half[v_axis];
                    Vec3::from_array(p)
                };
                let mut n = [0.0; 3];
                n[axis] = sign;
                let n = Vec3::from_array(n);
                let uv = |su: f64, sv: f64| [(su + 1.0) * half[u_axis], (sv + 1.0) * half[v_axis]];
                let a = m.push(corner(-1.0, -1.0), n, uv(-1.0, -1.0));
                let b = m.push(corner(1.0, -1.0), n, uv(1.0, -1.0));
                let c = m.push(corner(1.0, 1.0), n, uv(1.0, 1.0));
                let d = m.push(corner(-1.0, 1.0), n, uv(-1.0, 1.0));
                if sign > 0.0 {
                    m.triangles.push([a, b, c]);
                    m.triangles.push([a, c, d]);
                } else {
                    m.triangles.push([a, c, b]);
                    m.triangles.push([a, d, c]);
                }
            }
        }
        m
    }
}

/// A vertex after transformation into the camera frame, carrying the
/// attributes the rasteriser interpolates.
#[derive(Debug, Clone, Copy)]
pub struct CamVertex {
    /// Position in the optical frame.
    pub p: Vec3,
    /// Shaded colour (robot) or lighting factor in `[0]` (scene).
    pub color: [f32; 3],
    /// Face-local coordinates.
    pub uv: [f32; 2],
}

#[derive(Clone, Copy)]
struct ScreenVertex {
    x: f32,
    y: f32,
    inv_z: f32,
    /// Attributes divided by z for perspective-correct interpolation.
    color_z: [f32; 3],
    uv_z: [f32; 2],
}

fn lerp_vertex(a: &CamVertex, b: &CamVertex, t: f64) -> CamVertex {
    let tf = t as f32;
    CamVertex {
        p: a.p + (b.p - a.p) * t,
        color: [
            a.color[0] + (b.color[0] - a.color[0]) * tf,
            a.color[1] + (b.color[1] - a.color[1]) * tf,
            a.color[2] + (b.color[2] - a.color[2]) * tf,
        ],
        uv: [
            a.uv[0] + (b.uv[0] - a.uv[0]) * tf,
            a.uv[1] + (b.uv[1] - a.uv[1]) * tf,
        ],
    }
}

/// Clips a triangle against the near plane; returns 0, 1 or 2 triangles.
fn clip_near(tri: [CamVertex; 3], out: &mut Vec<[CamVertex; 3]>) {
    let inside = tri.map(|v| v.p.z >= NEAR_M);
    match inside.iter().filter(|&&b| b).count() {
        3 => out.push(tri),
        0 => {}
        _ => {
            let mut poly: Vec<CamVertex> = Vec::with_capacity(4);
            for i in 0..3 {
                let (a, b) = (&tri[i], &tri[(i + 1) % 3]);
                let (ia, ib) = (inside[i], inside[(i + 1) % 3]);
                if ia {
                    poly.push(*a);
                }
                if ia != ib {
                    let t = (NEAR_M - a.p.z) / (b.p.z - a.p.z);
                    poly.push(lerp_vertex(a, b, t));
                }
            }
            for i in 1..poly.len().saturating_sub(1) {
                out.push([poly[0], poly[i], poly[i + 1]]);
            }
        }
    }
}

fn to_screen(v: &CamVertex, k: &Intrinsics) -> ScreenVertex {
    let inv_z = 1.0 / v.p.z;
    ScreenVertex {
        x: (k.fx * v.p.x * inv_z + k.cx) as f32,
        y: (k.fy * v.p.y * inv_z + k.cy) as f32,
        inv_z: inv_z as f32,
        color_z: v.color.map(|c| c * inv_z as f32),
        uv_z: v.uv.map(|c| c * inv_z as f32),
    }
}

/// What a covered pixel receives.
pub enum Fill<'a> {
    /// Interpolated vertex colour, written with a part id (the robot).
    Shaded {
        /// Part id written to the id plane.
        id: u8,
    },
    /// A procedural material evaluated per pixel; vertex colour channel 0 is
    /// the lighting factor (the scene).
    Material(&'a dyn Fn(f32, f32) -> [f32; 3]),
    /// Blend over what is there without writing depth (glass): material
    /// gives the colour added, `keep` the fraction of the old colour kept.
    Blend {
        /// Fraction of the existing colour kept.
        keep: f32,
        /// Colour added, per pixel.
        material: &'a dyn Fn(f32, f32) -> [f32; 3],
    },
}

/// Rasterises triangles already in the camera frame.
pub fn draw_triangles(
    target: &mut Target,
    k: &Intrinsics,
    triangles: &[[CamVertex; 3]],
    fill: &Fill<'_>,
) {
    let mut clipped = Vec::with_capacity(4);
    for tri in triangles {
        // Back-face culling in the camera frame: skip faces turned away.
        let normal = (tri[1].p - tri[0].p).cross(tri[2].p - tri[0].p);
        if normal.dot(tri[0].p) >= 0.0 {
            continue;
        }
        clipped.clear();
        clip_near(*tri, &mut clipped);
        for t in &clipped {
            let s = [
                to_screen(&t[0], k),
                to_screen(&t[1], k),
                to_screen(&t[2], k),
            ];
            raster(target, &s, fill);
        }
    }
}

fn raster(target: &mut Target, v: &[ScreenVertex; 3], fill: &Fill<'_>) {
    let (w, h) = (target.width as f32, target.height as f32);
    let min_x = v[0].x.min(v[1].x).min(v[2].x).floor().max(0.0);
    let max_x = v[0].x.max(v[1].x).max(v[2].x).ceil().min(w - 1.0);
    let min_y = v[0].y.min(v[1].y).min(v[2].y).floor().max(0.0);
    let max_y = v[0].y.max(v[1].y).max(v[2].y).ceil().min(h - 1.0);
    if min_x > max_x || min_y > max_y {
        return;
    }
    let area = (v[1].x - v[0].x) * (v[2].y - v[0].y) - (v[1].y - v[0].y) * (v[2].x - v[0].x);
    if area.abs() < 1e-9 {
        return;
    }
    let inv_area = 1.0 / area;
    // Edge i is opposite vertex i: e_i(x, y) = a_i x + b_i y + c_i, normalised by the area
    // so that the three are the barycentric weights.
    let edge = |p: &ScreenVertex, q: &ScreenVertex| {
        let a = (p.y - q.y) * inv_area;
        let b = (q.x - p.x) * inv_area;
        let c = (p.x * q.y - p.y * q.x) * inv_area;
        (a, b, c)
    };
    let edges = [edge(&v[1], &v[2]), edge(&v[2], &v[0]), edge(&v[0], &v[1])];
    let width = target.width;
    for py in min_y as usize..=max_y as usize {
        let y = py as f32 + 0.5;
        // The span of x where all three weights are >= 0.
        let (mut lo, mut hi) = (min_x, max_x + 1.0);
        let mut empty = false;
        for (a, b, c) in edges {
            let at_y = b * y + c;
            if a.abs() < 1e-12 {
                if at_y < 0.0 {
                    empty = true;
                }
                continue;
            }
            let x0 = -at_y / a - 0.5;
            if a > 0.0 {
                lo = lo.max(x0.ceil());
            } else {
                hi = hi.min(x0.floor() + 1.0);
            }
        }
        if empty || lo >= hi {
            continue;
        }
        let row = py * width;
        for px in lo as usize..hi as usize {
            let x = px as f32 + 0.5;
            let w0 = (edges[0].0 * x + edges[0].1 * y + edges[0].2).max(0.0);
            let w1 = (edges[1].0 * x + edges[1].1 * y + edges[1].2).max(0.0);
            let w2 = (edges[2].0 * x + edges[2].1 * y + edges[2].2).max(0.0);
            let inv_z = w0 * v[0].inv_z + w1 * v[1].inv_z + w2 * v[2].inv_z;
            let i = row + px;
            if inv_z <= target.inv_depth[i] {
                continue;
            }
            let z = 1.0 / inv_z;
            let attr =
                |f: fn(&ScreenVertex) -> f32| (w0 * f(&v[0]) + w1 * f(&v[1]) + w2 * f(&v[2])) * z;
            match fill {
                Fill::Shaded { id } => {
                    target.color[i] = [
                        attr(|s| s.color_z[0]),
                        attr(|s| s.color_z[1]),
                        attr(|s| s.color_z[2]),
                    ];
                    target.inv_depth[i] = inv_z;
                    target.ids[i] = *id;
                }
                Fill::Material(material) => {
                    let light = attr(|s| s.color_z[0]);
                    let c = material(attr(|s| s.uv_z[0]), attr(|s| s.uv_z[1]));
                    target.color[i] = [c[0] * light, c[1] * light, c[2] * light];
                    target.inv_depth[i] = inv_z;
                    target.ids[i] = 0;
                }
                Fill::Blend { keep, material } => {
                    let c = material(attr(|s| s.uv_z[0]), attr(|s| s.uv_z[1]));
                    let old = target.color[i];
                    target.color[i] = [
                        old[0] * keep + c[0],
                        old[1] * keep + c[1],
                        old[2] * keep + c[2],
                    ];
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn k() -> Intrinsics {
        Intrinsics {
            fx: 100.0,
            fy: 100.0,
            cx: 50.0,
            cy: 50.0,
        }
    }

    fn vertex(x: f64, y: f64, z: f64) -> CamVertex {
        CamVertex {
            p: Vec3::new(x, y, z),
            color: [255.0, 0.0, 0.0],
            uv: [0.0, 0.0],
        }
    }

    /// A square facing the camera at 1 m covering x,y in [-0.1, 0.1]
    /// projects to the 20×20 pixel square around the centre.
    #[test]
    fn square_covers_expected_pixels() {
        let mut t = Target::new(100, 100);
        let (a, b, c, d) = (
            vertex(-0.1, -0.1, 1.0),
            vertex(0.1, -0.1, 1.0),
            vertex(0.1, 0.1, 1.0),
            vertex(-0.1, 0.1, 1.0),
        );
        // Counter-clockwise seen from the camera (looking along +z, y down).
        draw_triangles(
            &mut t,
            &k(),
            &[[a, d, c], [a, c, b]],
            &Fill::Shaded { id: 3 },
        );
        let covered = t.ids.iter().filter(|&&i| i == 3).count();
        assert_eq!(covered, 400);
        assert_eq!(t.ids[50 * 100 + 50], 3);
        assert_eq!(t.ids[39 * 100 + 50], 0);
        assert!((t.inv_depth[50 * 100 + 50] - 1.0).abs() < 1e-6);
    }

    #[test]
    fn nearer_surface_wins_and_back_faces_are_culled() {
        let mut t = Target::new(100, 100);
        let far = [
            vertex(-0.5, -0.5, 2.0),
            vertex(-0.5, 0.5, 2.0),
            vertex(0.5, 0.5, 2.0),
        ];
        let near = [
            vertex(-0.5, -0.5, 1.0),
            vertex(-0.5, 0.5, 1.0),
            vertex(0.5, 0.5, 1.0),
        ];
        draw_triangles(&mut t, &k(), &[near], &Fill::Shaded { id: 1 });
        draw_triangles(&mut t, &k(), &[far], &Fill::Shaded { id: 2 });
        assert!(t.ids.iter().all(|&i| i != 2));
        let reversed = [near[0], near[2], near[1]];
        let mut t2 = Target::new(100, 100);
        draw_triangles(&mut t2, &k(), &[reversed], &Fill::Shaded { id: 1 });
        assert!(t2.ids.iter().all(|&i| i == 0));
    }

    #[test]
    fn triangles_crossing_the_near_plane_are_clipped_not_dropped() {
        let mut t = Target::new(100, 100);
        let tri = [
            vertex(-0.2, 0.3, 0.01),
            vertex(-0.2, 0.3, 2.0),
            vertex(0.2, 0.3, 2.0),
        ];
        // Floor-like triangle below the camera, running from behind the near plane outwards.
        let tri = [tri[0], tri[2], tri[1]];
        draw_triangles(&mut t, &k(), &[tri], &Fill::Shaded { id: 4 });
        let n = t.ids.iter().filter(|&&i| i == 4).count();
        assert!(n > 100, "{n}");
    }

    #[test]
    fn meshes_are_closed_and_outward() {
        for mesh in [Mesh::cylinder(0.06, 0.3, 16), Mesh::cuboid([0.1, 0.2, 0.3])] {
            for tri in &mesh.triangles {
                let [a, b, c] = tri.map(|i| mesh.positions[i as usize]);
                let n = (b - a).cross(c - a);
                let centroid = (a + b + c) * (1.0 / 3.0);
                assert!(n.dot(centroid) > 0.0, "inward face");
            }
        }
    }
}
